# best point of the sweep in results/tuning/pendulum/appo: lr=0.0003, ent_coef=0, final return -185.3 +- 11.0 over 3 seed(s)
env: pendulum
method: appo
algo: ppo
image_size: 64
frame_stack: 4
last_action: false
total_steps: 500000
num_envs: 64
num_evals: 20
eval_envs: 16
checkpoint_every: 20
k: 0
k_max: 4
beta: 1.0
lr: 0.0003
lr_decay: 0.0
gamma: 0.95
max_grad_norm: 0.5
reward_scale: 0.1
pretrain_frac: 0.5
conv:
- - 32
  - 8
  - 4
- - 64
  - 4
  - 2
- - 64
  - 3
  - 1
hidden: 256
cnn_dtype: bfloat16
conv_impl: im2col
deterministic: false
state_scale:
- 1.0
- 1.0
- 4.0
buffer_size: 50000
batch_size: 128
learning_starts: 5000
train_every: 1
keep_terminal: 0
huber_delta: 0.0
target_every: 1000
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
eps_duration_max: 1
eps_duration_mu: 2.0
rollout_len: 32
epochs: 3
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.0
vf_coef: 0.5
