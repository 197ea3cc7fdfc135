# Continuous CartPole from pixels with PPO (the paper's algorithm for continuous actions).
# A starting point from the Pendulum config, with beta from a CPU run and last_action from the GPU grid.
algo: ppo
image_size: 64
frame_stack: 4
total_steps: 1000000   # the true state is level from 491k (8 CPU seeds); 5 CPU runs of pixel PSRL-0 at 1M and beta 100 (seeds 0 to 2) reached 500 by 541k and ended there (RESULTS.md)
num_envs: 64
num_evals: 20
eval_envs: 16
k_max: 4
beta: 100.0   # one CPU seed at 1M steps: g's MSE 0.150 at beta 1, 0.009 at 100, and 500 reached sooner (RESULTS.md, nineteenth session)
last_action: true   # the 8-seed grid on an H100 (thirty-eighth session): PSRL-0's g 8 times closer to s (0.00072 against 0.0056) and AUC 433 against 401 (REPRODUCTION.md)
lr: 3.0e-4
gamma: 0.99
max_grad_norm: 0.5
reward_scale: 1.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # as in the CartPole and Pendulum configs, whose runs learned with it
state_scale: [1.0, 1.5, 0.1, 1.5]   # x, x_dot, theta, theta_dot
rollout_len: 32
epochs: 4
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.0
vf_coef: 0.5
