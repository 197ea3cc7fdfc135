# CartPole-v1 from pixels with DDQN; the reasons for each value: docs/configs.md#cartpole
algo: ddqn
image_size: 64
frame_stack: 4
last_action: true   # frames fix s_{t-1}; the marker gives the last push
total_steps: 1000000   # 300k was too short
num_envs: 64   # batch_size / num_envs = 2 gradient samples per env step
num_evals: 20
eval_envs: 16
k_max: 4
beta: 100.0   # at 1 the RL gradient swamps g
lr: 5.0e-4
lr_decay: 0.5   # the rate falls linearly to half
gamma: 0.99
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores
state_scale: [1.0, 1.5, 0.1, 1.5]   # x, x_dot, theta, theta_dot: g predicts s / state_scale
buffer_size: 50000
keep_terminal: 1000   # the newest failures outlive the buffer
batch_size: 128
learning_starts: 5000
train_every: 1
target_every: 4000   # a copy every 62 updates
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
