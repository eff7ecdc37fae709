"""``python -m vibsep_core.cli``: the ``vibsep`` command."""

import sys

from . import main

sys.exit(main())
