"""The experta host: the loader of rule files, the engine class and its agenda."""
