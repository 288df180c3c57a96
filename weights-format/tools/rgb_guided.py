#!/usr/bin/env python3
"""Command line of ``depthc_models.files.rgb_guided`` (the same as ``python3 -m depthc_models.files.rgb_guided``); ``--help``
lists its options."""

from depthc_models.files.rgb_guided import main

if __name__ == "__main__":
    main()
