"""``python -m dsmod.cli``: the ``dsmod`` command."""

from . import main

raise SystemExit(main())
