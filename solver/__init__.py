"""solidsph solver: stabilised total-Lagrangian SPH for first-order solid dynamics."""

__version__ = "0.1.0"
