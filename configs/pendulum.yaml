# Pendulum-v1 from pixels with PPO (the paper's algorithm for continuous actions).
# Measured on an H100 (RESULTS.md): PSRL-0 -247.2 +- 158.0 at 500k env steps, at 339k env steps/s.
algo: ppo
image_size: 64
frame_stack: 4
total_steps: 500000   # 8-seed means of -323 to -219 by 250k, every method (RESULTS.md)
num_envs: 64
num_evals: 20
eval_envs: 16
k_max: 4
beta: 1.0
lr: 3.0e-4
gamma: 0.95
max_grad_norm: 0.5
reward_scale: 0.1
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores; float32 parameters and heads (BENCHMARKS.md)
state_scale: [1.0, 1.0, 4.0]   # cos, sin, theta_dot
rollout_len: 32
epochs: 3   # 4 epochs: 272k env steps/s, 3: 339k, with a similar mean return (RESULTS.md)
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.0
vf_coef: 0.5
