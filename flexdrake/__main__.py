"""``python -m flexdrake`` is the ``flexdrake`` command."""

import sys

from flexdrake.cli import main

sys.exit(main())
