"""``python -m vigateway`` runs the command line."""

import sys

from vigateway.cli import main

sys.exit(main())
