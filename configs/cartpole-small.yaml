# `make train`: CartPole from 36x36 pixels with DDQN, small enough for a 2-core CPU.
algo: ddqn
image_size: 36
frame_stack: 2
total_steps: 50000
num_envs: 8
num_evals: 8
eval_envs: 8
k_max: 4
beta: 1.0
lr: 1.0e-3
gamma: 0.99
conv: [[16, 8, 4], [32, 4, 2]]
hidden: 64
state_scale: [1.0, 1.5, 0.1, 1.5]
buffer_size: 10000
batch_size: 64
learning_starts: 1000
train_every: 1
target_every: 500
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 10000
