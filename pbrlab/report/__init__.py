"""Figures and the reproduce report: rendering only (the studies are computed in :mod:`pbrlab.study`).

matplotlib is imported only inside this package.
"""
