"""validation: declarative scenes, solver assembly from declared effects, writers (VTK, H5MD), CLI."""
