"""pfjax: PF-Track (CVPR 2023) as pure JAX functions over a fixed-capacity tracker state."""
__version__ = "0.1.0"
