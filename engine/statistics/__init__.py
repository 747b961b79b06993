"""Pure statistics over arrays: guidance, planning, simulation, normality, blocked model."""
