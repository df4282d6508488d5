"""``python -m cranejax.cli`` is the ``cranejax`` command (as ``python -m cranejax``)."""

import sys

from cranejax.cli import main

sys.exit(main())
