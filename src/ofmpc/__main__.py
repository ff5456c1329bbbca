"""``python -m ofmpc``: the ``ofmpc`` command."""

import sys

from .cli import main

sys.exit(main())
