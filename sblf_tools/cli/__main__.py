"""``python -m sblf_tools.cli``: the ``sblf`` command."""

from .commands import main

raise SystemExit(main())
