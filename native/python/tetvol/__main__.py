# SPDX-License-Identifier: GPL-3.0-or-later
import sys

from .cli import main

if __name__ == "__main__":   # (worker processes that import the main module, as Dask's may, run nothing)
    sys.exit(main())
