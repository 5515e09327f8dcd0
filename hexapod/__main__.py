"""``python -m hexapod``: the ``hexapod`` command."""

import sys

from hexapod._entry import main

sys.exit(main())
