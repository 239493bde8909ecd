"""``python -m omnilab`` is the ``omnilab`` command."""

from omnilab.cli import main

raise SystemExit(main())
