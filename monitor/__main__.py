"""`python -m monitor` is the same as the `stabmon` command."""

from monitor.cli import main

raise SystemExit(main())
