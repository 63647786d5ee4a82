"""Peer adapters: one module per library kbref is checked against (OpenCV fisheye and standard,
mrcal, kbref's Octave implementation / the authors' toolbox), one contract (base.py)."""
