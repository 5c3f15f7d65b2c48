"""Yuan's mathematics with no Drake systems: quaternions, the per-tick formulas, J⁺, the laws,
the closed forms of eq. 22, the named choices, the gains and the failures a law can raise."""
