# MountainCar-v0 from pixels with DDQN (the paper's algorithm for few discrete actions).
# RL settings from the true state on the CPU: with ez-greedy exploration (eps_duration_*), rl-zoo's
# lr, gamma, target period and buffer reached the flag on 16 of 16 seeds in 300k env steps, against
# 0 of 8 with plain epsilon-greedy; from pixels PSRL-0 reached it on 4 of 4 CPU seeds (RESULTS.md,
# twenty-sixth and twenty-seventh sessions). Not yet run on the GPU.
algo: ddqn
image_size: 64
frame_stack: 4
total_steps: 300000
num_envs: 32
num_evals: 20
eval_envs: 16
k_max: 4
beta: 1000.0   # at 1 the TD gradient swamps g (MSE 0.024 against 0.0008 at 100, ninth session); 1000 gave 1e-4 (fourteenth, RESULTS.md)
lr: 1.0e-3
gamma: 0.98
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # as in the CartPole and Pendulum configs, whose runs learned with it
state_scale: [0.5, 0.035]   # position, velocity: g predicts s / state_scale
buffer_size: 10000
batch_size: 128
learning_starts: 1000
train_every: 1
target_every: 600
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
eps_duration_max: 100   # ez-greedy: each random action held n <= 100 steps, P(n) ~ n^-1.5 (psrl_jax.exploration)
eps_duration_mu: 1.5
