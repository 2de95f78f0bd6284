"""UED algorithms: the Algorithm contract and registry, the shared Learner, the population loop
(ACCEL, PLR, DR), the learned generators (PAIRED, Minimax) and their checkpoints."""
