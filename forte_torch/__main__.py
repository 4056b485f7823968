"""``python -m forte_torch`` runs the ``forte`` command."""

from forte_torch.cli import main

raise SystemExit(main())
