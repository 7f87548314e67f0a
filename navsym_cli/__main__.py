"""``python -m navsym_cli``: the ``navsym`` command."""

import sys

from navsym_cli import main

sys.exit(main())
