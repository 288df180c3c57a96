#!/usr/bin/env python3
"""Command line of ``depthc_models.ipbasic`` (the same as ``python3 -m depthc_models.ipbasic``); ``--help``
lists its options."""

from depthc_models.ipbasic import main

if __name__ == "__main__":
    main()
