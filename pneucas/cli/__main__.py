"""``python -m pneucas.cli ARGS...``: the command line without the console script's Ctrl-C guard."""

import sys

from . import main

sys.exit(main())
