methods:   # chosen by python -m psrl_jax.tune (docs/sweeps.md)
  true-state: {lr: 0.0009, ent_coef: 0}
  e2e: {lr: 0.0003, ent_coef: 0.01}
  e2e-bottleneck: {lr: 0.0003, ent_coef: 0}
  appo: {lr: 0.0003, ent_coef: 0}
  psrl: {lr: 0.0009, beta: 100}
