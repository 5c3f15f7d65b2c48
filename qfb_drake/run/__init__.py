"""One run: the configuration, the closed-loop Diagram, the simulation with its logs, the
closed-form reference and the run-health record."""
