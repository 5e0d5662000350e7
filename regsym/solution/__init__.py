"""Solutions: the protocol every solver's result follows ((w, mu) -> the steady state, where it is
valid), what they share (trim, solvability, Fourier series, feedforwards, accuracy, loading),
and the solvers: ``baseline`` (Taylor, orbit and disc collocation, Ipopt) and ``pinn``."""
