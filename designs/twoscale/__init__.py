"""Two-scale topology optimization with microstructures (Zhu et al. 2017)."""
