#!/usr/bin/env python3
"""Command line of ``depthc_models.convert`` (the same as ``python3 -m depthc_models.convert``); ``--help``
lists its options."""

from depthc_models.convert import main

if __name__ == "__main__":
    main()
