"""Stage 1 (``dnia options``): generating a clip's five choices A-E, their JSON schema, checks, outcome and table."""
