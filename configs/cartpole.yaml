# CartPole-v1 from pixels with DDQN (the paper's algorithm for few discrete actions).
# 8 seeds, 1M env steps (RESULTS.md). lr 2.5e-4 decaying to 0 gave PSRL-0 361 to 487 over five runs
# (every seed reaches 500; one or two fall back by the last evaluation) and the true state 348 to 450;
# lr 5e-4 decaying to half gave the true state 497.2, 444.3, 479.2 and 464.9 (56 seeds in four programs).
# Keeping 1,000 terminal transitions apart ended the true state at 500 on 31 of 32 seeds, against 27 (tenth session, CPU).
# With it, 64 envs (2 gradient samples per env step, half the updates of 32 envs) ended 16 of 16 true-state seeds
# at 500, as 32 envs did; three pixel seeds ended at 455, 435 and 215, each at 500 in 3 to 6 of 20 evaluations
# (twentieth session, CPU): the cheaper setting for 300k env steps/s. Beta 100 ended pixel seeds 0 to 3 at
# 500, 500, 500 and 142 (seeds 0 to 2 at beta 1: 455, 435, 215), g's MSE 0.03 to 0.06 against 0.21 to 0.24
# (twenty-first session, CPU). With last_action seeds 0 to 3 ended at 500, 500, 480 and 500, 35 of their last
# 40 evaluations at 475 or more against 19 without, and seeds 4 to 7 at 500: 497.5 over seeds 0 to 7 (twenty-second to
# twenty-fifth sessions, CPU).
algo: ddqn
image_size: 64
frame_stack: 4
last_action: true   # explicit Euler: a frame stack fixes s_{t-1}, and only the last action gives s_t's velocities
total_steps: 1000000   # 300k was too short (281.8 +- 201.0)
num_envs: 64   # batch_size / num_envs = 2 gradient samples per env step
num_evals: 20
eval_envs: 16
k_max: 4
beta: 100.0   # at 1 the TD gradient swamps g: final x_dot MSE 0.29 to 0.48, theta_dot 0.26 to 0.44 (0.04 to 0.08 and 0.08 to 0.17 at 100)
lr: 5.0e-4
lr_decay: 0.5   # the rate falls linearly to half: holds the policy DDQN otherwise loses late (RESULTS.md)
gamma: 0.99
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores; float32 parameters and heads (BENCHMARKS.md)
state_scale: [1.0, 1.5, 0.1, 1.5]   # x, x_dot, theta, theta_dot: g predicts s / state_scale
buffer_size: 50000
keep_terminal: 1000   # the newest failures outlive the buffer: without them the agents that stop failing fall back
batch_size: 128
learning_starts: 5000
train_every: 1
target_every: 4000   # a copy every 62 updates, as 2000 at 32 envs
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
