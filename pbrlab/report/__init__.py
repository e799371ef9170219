"""Figures and the reproduce report. matplotlib is imported only inside this package."""
