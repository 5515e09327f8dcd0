"""Speed, memory and accuracy benchmark: writes docs/bench.{json,md} and docs/accuracy_speed.png.

    python scripts/bench.py [--quick] [--workers 2] [--repeats 3] [--out docs]

The same as ``hexapod bench``; see :mod:`hexapod.bench` for what is measured. The full run
takes about half an hour on a 2-core machine (the accuracy section's 1e-6 s references).
"""

import sys

from hexapod.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
