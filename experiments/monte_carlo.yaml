# The Monte Carlo over SO(3): every law × feedback form × sign policy from the same N initial
# errors drawn uniformly on S³ (uniform on SO(3), half of them with the desired quaternion in
# the opposite hemisphere), on the free hand (J = I: eqs. 21–24 and 35–36 exactly).
#   qfb sweep run experiments/monte_carlo.yaml --store results/monte_carlo/runs.sqlite --workers 2
#   python experiments/monte_carlo.py --workers 2      (the same, plus the tables and figures)
name: monte_carlo
seed: 0
draws: 1000
base:
  arm: free_hand
  duration: 30.0          # s
  control_period: 0.01    # s; the exact free-hand step over each held period
  log_period: 0.02        # s
  K0: 1.0                 # rate law K0 = I; acceleration law k0 = 1 (eq. 40 / 44)
  Kw: 2.0                 # acceleration law
grid:
  law: [rate, acceleration]
  feedback: [quaternion, euler]
  sign_policy: [continuous, shortest, hybrid]
random:
  initial_error: uniform_so3
tolerance_deg: 1.0        # converged: error angle below 1° at T
executor: auto            # the batch stepper (free hand)
