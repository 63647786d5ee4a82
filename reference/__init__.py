"""kbref — the Kannala–Brandt (TPAMI 2006) generic camera model, equation by equation, and its tools.

The repository's reference/ folder is this package (pyproject.toml maps it to the import name
``kbref``; compare/ is ``kbref.compare``). The paper's modules, in paper order (docs/equations.md
is the index):

- ``params``          the 23-parameter layout (Section 2.2) and the p6 ⊂ p9 ⊂ p23 masks
- ``projections``     the classical projections, Eqs. (1)–(5), and Mičušík's M1/M2 (Section 3)
- ``radial``          r(θ), Eq. (6), its derivative, θmax and the inverse θ(r) (Section 2.1)
- ``asymmetric``      Δr and Δt, Eqs. (8)–(9)
- ``forward``         Eqs. (7), (10)–(12) and the Jacobians ∂m/∂X, ∂m/∂p
- ``backward``        Eqs. (13)–(16), the exact inverse, the backward-model error (Section 5)
- ``geometry``        rotations and homographies (not in the paper)
- ``initialization``, ``calibration``, ``prediction``, ``solver``: Section 4; ``centroid``: Eq. (19)

The product around them (NOT IN PAPER): ``compute`` (the one place the compiled engine or the numpy
reference is chosen), ``cli`` (the ``kbref`` command), ``oracle`` (the conformance check as a Python
API), ``vectors`` and ``check`` (the conformance files and their grader), ``importers``,
``interchange`` and ``conversions`` (other tools' files and conventions), ``io``, ``errors``.
"""
if __name__ != "kbref":
    raise ImportError(f"this package is imported as 'kbref' (pip install -e . or make setup), not as {__name__!r}")
__version__ = "0.2.0"
