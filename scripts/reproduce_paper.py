"""Reproduce the paper's study: writes runs/study-paper/ (report, figures, tables), or the
shipped docs/study/ when asked:

    python scripts/reproduce_paper.py [--quick] [--workers 2] --out docs/study

The same as ``hexapod study paper``; see :mod:`hexapod.studies.paper`. About 15 minutes on 2 cores.
"""

import sys

from hexapod.cli import main

if __name__ == "__main__":
    sys.exit(main(["study", "paper", *sys.argv[1:]]))
