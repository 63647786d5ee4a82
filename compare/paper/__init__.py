"""The paper's experiments, reproduced: Table 1 and Figs. 1–2 (Section 3), Table 2 and Fig. 3
(Section 5.1), Table 3 and Figs. 4–5 (Section 5.2), Section 5.3 and Fig. 6, toolbox parity."""
