"""Application-free parts of the ModalMorph Slicer module (importable without :mod:`slicer`)."""
