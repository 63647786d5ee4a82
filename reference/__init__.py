"""kbref.reference — the Kannala–Brandt (TPAMI 2006) generic camera model, equation by equation.

Modules, in paper order (docs/equations.md is the index):

- ``params``          the 23-parameter layout (Section 2.2) and the p6 ⊂ p9 ⊂ p23 masks
- ``projections``     the classical projections, Eqs. (1)–(5), and Mičušík's M1/M2 (Section 3)
- ``radial``          r(θ), Eq. (6), its derivative, θmax and the inverse θ(r) (Section 2.1)
- ``asymmetric``      Δr and Δt, Eqs. (8)–(9)
- ``forward``         Eqs. (7), (10)–(12) and the Jacobians ∂m/∂X, ∂m/∂p
- ``backward``        Eqs. (13)–(16), the exact inverse, the backward-model error (Section 5)
- ``geometry``        rotations and homographies (not in the paper)
"""
__version__ = "0.1.0"
