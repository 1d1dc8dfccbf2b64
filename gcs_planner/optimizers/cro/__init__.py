"""Chemical Reaction Optimization (Lam & Li): configuration, state, engines, reactions."""
