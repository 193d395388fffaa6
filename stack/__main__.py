"""``python -m stack`` runs the CLI."""

from stack.cli.main import main

raise SystemExit(main())
