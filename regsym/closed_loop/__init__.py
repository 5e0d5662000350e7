"""The closed loop: simulation of the plant with a feedforward and a stabilizer, the Omega
estimator, the paper's PD law, the grid experiment, its report and figures."""

DISCRETE_STEPS = 600  # a discrete-time run's default number of samples (simulate's and the grid's)
