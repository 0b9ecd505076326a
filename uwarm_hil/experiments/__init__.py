"""The paper's experiment and what is built on it: the gain procedure, the fair comparison,
Monte Carlo campaigns, the plant-spread campaign, worker pools."""
