"""Working-memory schema, the parameter space, and the persistent store."""
