"""Simulation of the impact: JKR single-particle dynamics, a DEM-grade check of Eq. 12."""
