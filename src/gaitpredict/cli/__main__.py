"""``python -m gaitpredict.cli``: the same command line as ``gaitpredict``."""

import sys

from gaitpredict.cli import main

sys.exit(main())
