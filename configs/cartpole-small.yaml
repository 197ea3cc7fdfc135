# `make train`: CartPole from 36x36 pixels with DDQN, small enough for a 2-core CPU.
algo: ddqn
image_size: 36
frame_stack: 3   # with 2 (and the velocities scaled by 1.5) g's MSE ended at 0.134, not 0.081
last_action: true   # the frames fix s_{t-1}; the marker gives the last push
total_steps: 50000
num_envs: 8
num_evals: 8
eval_envs: 8
k_max: 4
beta: 100.0   # at 1 the RL gradient swamps g (MSE 0.29)
lr: 1.0e-3
gamma: 0.99
conv: [[16, 8, 4], [32, 4, 2]]
hidden: 64
state_scale: [1.0, 1.0, 0.1, 1.0]   # the velocities weigh as in the raw MSE
buffer_size: 10000
batch_size: 64
learning_starts: 1000
train_every: 1
target_every: 500
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 10000
