"""RICM: contact detection, radial profiles, contact radii a0 and Gamma by Eq. 14."""
