"""granmod: elasticity of dense granular packings."""

__version__ = "0.1.0"
