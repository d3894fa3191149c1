"""``python -m falcon_twin ARGS``: the ``falcon-twin`` command line."""

import sys

from falcon_twin.cli import main

sys.exit(main())
