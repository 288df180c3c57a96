#!/usr/bin/env python3
"""Command line of ``depthc_models.files.dav2`` (the same as ``python3 -m depthc_models.files.dav2``); ``--help``
lists its options."""

from depthc_models.files.dav2 import main

if __name__ == "__main__":
    main()
