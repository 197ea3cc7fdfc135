env: mountaincar
method: true-state
algo: ddqn
image_size: 64
frame_stack: 4
last_action: false
total_steps: 300000
num_envs: 32
num_evals: 20
eval_envs: 16
checkpoint_every: 20
k: 0
k_max: 4
beta: 1000.0
lr: 0.001
lr_decay: 0.0
gamma: 0.98
max_grad_norm: 10.0
reward_scale: 1.0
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
- 0.5
- 0.035
buffer_size: 10000
batch_size: 128
learning_starts: 1000
train_every: 1
keep_terminal: 0
huber_delta: 0.0
target_every: 600
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
eps_duration_max: 100
eps_duration_mu: 1.5
rollout_len: 128
epochs: 4
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.01
vf_coef: 0.5
