"""Control-side plant models: regressors, Lie-derivative terms, bounds."""
