"""Search: where the target may be while nobody sees it, and where the fleet looks for it."""
