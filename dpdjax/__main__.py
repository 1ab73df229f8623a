"""``python -m dpdjax ...``: the same as the ``dpdjax`` command (`dpdjax.cli.main`)."""

import sys

from dpdjax.cli import main

sys.exit(main())
