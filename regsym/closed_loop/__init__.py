"""The closed loop: simulation of the plant with a feedforward and a stabilizer, the Omega
estimator, the paper's PD law, the grid experiment, its report and figures."""
