"""The batch: a whole Kinetic Adhesion Test folder end to end, with cache and reports."""
