"""``saguri demo``: the whole agent on one machine, on objects it has never seen."""
