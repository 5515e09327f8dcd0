"""Speed, memory and accuracy benchmark: writes bench.{json,md} and accuracy_speed.png into
runs/bench/, or the shipped docs/ when asked:

    python scripts/bench.py [--quick] [--workers 2] [--repeats 3] --out docs

The same as ``hexapod bench``; see :mod:`hexapod.studies.bench` for what is measured. The full run
takes about twenty minutes on a 2-core machine (the convergence section's 5e-7 s references),
plus about half an hour for the random sample (24 3-s walks against 1e-6 s references).
"""

import sys

from hexapod.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
