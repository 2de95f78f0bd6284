"""The population side of UED: the level population, selection, and what a rollout records."""
