"""topo_nav."""
