"""The spread campaign (issue 25): every law with its tuned gains and the operating point's
estimator, over thousands of drawn plants, currents and references.  ``kernel`` is the
compiled closed loop (model-aided observer, bias cancellation, any reference shape), which
the batch simulator (``uwarm_hil.simulation.batch``) does not have; ``references`` the shapes."""
