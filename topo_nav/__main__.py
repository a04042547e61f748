"""``python -m topo_nav``: the ``topo-nav`` command."""

from .cli import main

raise SystemExit(main())
