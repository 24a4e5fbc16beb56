"""The paper's least squares: the method (its Monte Carlo, Tables 2-5 and
Figures 2-3 are studies: planck_bayes/studies/)."""
