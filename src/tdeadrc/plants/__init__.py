"""Plant models: LTI realisations and nonlinear models given as expressions or functions. Knows nothing of the simulation loop."""
