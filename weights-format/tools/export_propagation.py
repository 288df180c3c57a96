#!/usr/bin/env python3
"""Command line of ``depthc_models.files.propagation`` (the same as ``python3 -m depthc_models.files.propagation``); ``--help``
lists its options."""

from depthc_models.files.propagation import main

if __name__ == "__main__":
    main()
