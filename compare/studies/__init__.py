"""Studies beyond the paper: every model on every camera (comparison), robustness, the behaviour
atlas at the edges of the field, and speed (bench)."""
