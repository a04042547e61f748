"""Subcommands of ``topo-nav``: each module registers one parser and a ``run(args)``."""
