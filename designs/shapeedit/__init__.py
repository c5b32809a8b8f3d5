"""Stress-reducing shape edits on quadratic-tet meshes (paper 004, Xie et al.)."""
