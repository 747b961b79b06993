"""``python -m engine.cli``: the ``teacher`` command."""

import sys

from engine.cli import main

sys.exit(main())
