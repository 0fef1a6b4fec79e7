"""``python -m hsim``: the command-line interface."""

from hsim.cli import main

raise SystemExit(main())
