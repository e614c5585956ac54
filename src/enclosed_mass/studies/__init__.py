"""Studies and reports: a layer on top of the library (nothing below imports it)."""
