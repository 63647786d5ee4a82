"""kbref.compare (the compare/ folder) runs kbref beside its peers and tabulates; it computes no model maths.

- ``tables``       the driver of ``make tables``
- ``peers/``       one adapter per peer library, one contract (peers/base.py)
- ``paper/``       the paper's tables and figures
- ``studies/``     comparisons and studies beyond the paper
- ``common/``      what the experiments share: paths and measures, report, plotting, fixture import
"""
if __name__ != "kbref.compare":
    raise ImportError(f"this package is imported as 'kbref.compare', not as {__name__!r}")
