#!/usr/bin/env python3
"""Command line of ``depthc_models.files.eirnet`` (the same as ``python3 -m depthc_models.files.eirnet``); ``--help``
lists its options."""

from depthc_models.files.eirnet import main

if __name__ == "__main__":
    main()
