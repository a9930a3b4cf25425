"""The paper's evaluation pipeline: prompts -> scorers -> metrics -> report."""
