# Acrobot-v1 from pixels with DDQN; the reasons for each value: docs/configs.md#acrobot
algo: ddqn
image_size: 64
frame_stack: 4
total_steps: 1000000
num_envs: 32
num_evals: 20
eval_envs: 16
k_max: 4
beta: 100.0   # at 1 the RL gradient swamps g
lr: 1.0e-3
lr_decay: 1.0   # the rate falls linearly to 0
gamma: 0.99
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores
state_scale: [1.0, 1.0, 1.0, 1.0, 4.0, 8.0]   # cos/sin t1, t2, t1_dot, t2_dot: g predicts s / state_scale
buffer_size: 50000
batch_size: 128
learning_starts: 5000
train_every: 1
target_every: 2000
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
