"""TEACHER's rule files: one concern per file, plain experta rule mixins."""
