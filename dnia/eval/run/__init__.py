"""One evaluation run (``dnia eval``): the runner, its plan, and what it reads (current record, readiness, clip selection, audio inputs)."""
