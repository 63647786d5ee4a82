"""``python -m kbref …`` is the ``kbref`` command (``cli.main``)."""
import sys

from .cli import main

sys.exit(main())
