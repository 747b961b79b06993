"""TEACHER's inference host: builds the engine from rule files, drives it to the deadline,
guidance statistics, planning, simulation, executors, command line and reports."""
