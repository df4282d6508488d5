"""``python -m cranejax.cli``: the same as the ``cranejax`` command."""

import sys

from . import main

sys.exit(main())
