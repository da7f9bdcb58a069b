"""Stage 1-2 of the method: finite-element models of a shape (Sclaroff's Gaussian element, bar trusses) and their vibration modes."""
