"""``python -m navsym``: the ``navsym`` command (the same entry point as the console script)."""

import sys

from navsym._entry import main

sys.exit(main())
