"""Cross-checks of jaxcal against other implementations (COLMAP's bundle adjuster in colmap.py)."""
