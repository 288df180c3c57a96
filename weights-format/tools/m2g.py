#!/usr/bin/env python3
"""Command line of ``depthc_models.files.m2g`` (the same as ``python3 -m depthc_models.files.m2g``); ``--help``
lists its options."""

from depthc_models.files.m2g import main

if __name__ == "__main__":
    main()
