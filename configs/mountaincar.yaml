# MountainCar-v0 from pixels with DDQN (the paper's algorithm for few discrete actions).
# Not yet tuned on the GPU: a starting point from the CartPole config.
algo: ddqn
image_size: 64
frame_stack: 4
total_steps: 300000
num_envs: 32
num_evals: 20
eval_envs: 16
k_max: 4
beta: 1000.0   # at 1 the TD gradient swamps g (MSE 0.024 against 0.0008 at 100, ninth session); 1000 gave 1e-4 (fourteenth, RESULTS.md)
lr: 2.5e-4
gamma: 0.99
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # as in the CartPole and Pendulum configs, whose runs learned with it
state_scale: [0.5, 0.035]   # position, velocity: g predicts s / state_scale
buffer_size: 50000
batch_size: 128
learning_starts: 5000
train_every: 1
target_every: 2000
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
