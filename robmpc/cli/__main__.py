"""``python -m robmpc.cli`` runs the command line (same as ``robmpc`` and ``python -m robmpc``)."""

import sys

from robmpc.cli.main import main

sys.exit(main())
