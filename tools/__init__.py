"""The benchmarks and scripts of topo_nav; :mod:`tools.kit` is what they share."""
