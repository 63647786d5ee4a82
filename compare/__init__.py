"""compare/ runs kbref's reference/ beside its peers and tabulates; it computes no model maths.

- ``tables``       the driver of ``make tables``
- ``conversions``  every unit and convention change between kbref and a peer
- ``interchange``  kbref calibrations to and from the peers' camera files
- ``peers/``       one adapter per peer library, one contract (peers/base.py)
- ``paper/``       the paper's tables and figures
- ``studies/``     comparisons and studies beyond the paper
- ``common/``      what the experiments share: paths and measures, report, plotting, fixture import
"""
