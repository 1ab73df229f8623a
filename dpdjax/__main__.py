"""``python -m dpdjax ...``: the same command line as the ``dpdjax`` script."""

import sys

from dpdjax.cli import main

sys.exit(main())
