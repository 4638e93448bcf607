"""The checks of the exercises, one module per chapter (``book.exercises`` names them)."""
