"""numba kernels: neighbour list, contact forces, integrators. No pydantic, h5py or rich here."""
