"""Readers and writers of bundle-adjustment problems (BAL; COLMAP in colmap.py).

Readers return `jaxcal.ba.BundleProblem` and raise `FormatError` (a ValueError) naming the
file, the line and the offending token, so a user can open the file at that line and fix it.
"""

from ._errors import FormatError as FormatError
from .bal import read_bal as read_bal
from .bal import write_bal as write_bal
