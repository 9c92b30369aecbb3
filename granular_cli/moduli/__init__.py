"""Elastic moduli E, G, A three ways: fabric (method 1), incremental probes (method 2), Hessian (method 3)."""
