methods:   # chosen by python -m psrl_jax.tune (docs/sweeps.md)
  true-state: {lr: 0.003, eps_decay_steps: 50000}
  e2e: {lr: 0.001, eps_decay_steps: 50000}
  e2e-bottleneck: {lr: 0.001, eps_decay_steps: 50000}
  adqn: {lr: 0.001, eps_decay_steps: 50000}
  psrl: {lr: 0.001, beta: 1000}
