"""How the estimates adapt beyond the paper's rates: the rate modifications of robust mode
(:mod:`.modifications`: gain ramp, normalised gradient, dead zone, leakage), pure kernels the
laws (:mod:`visadapt.laws`) call."""
