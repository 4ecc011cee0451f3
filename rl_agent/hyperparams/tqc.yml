# `kuka-cell train-agent --algo tqc`: the settings of each task family (rl_agent.hyperparams). A flag on the
# command line wins over an entry here. Where a value equals sb3-contrib's TQC default it is written anyway,
# so that this file alone says what a run used.
#
# pick: sb3-contrib's defaults on one environment, on raw observations and rewards. Measured on pick 3 `sens`
# (docs/results/learners.md): success on the training cell against env steps and wall time, three seeds.
pick:
  normalize: false        # VecNormalize (PPO's default) slowed TQC about fivefold: pick 3 `sens`, seed 1, the mean
                          # episode reward reached -35 after 26,660 env steps normalised, after 4,570 raw
  n_envs: 1               # one environment: an off-policy update per env step, where PPO wants many
  net: [256, 256]         # sb3-contrib's default for TQC's actor and critics
  batch_size: 256
  learning_rate: 3.0e-4
  buffer_size: 1000000
  learning_starts: 100
  train_freq: 1
  gradient_steps: 1
  tau: 0.005
  gamma: 0.99
  top_quantiles_to_drop: 2
  checkpoint_every: 5000  # a point of the time-to-result curve every 5,000 env steps
# place: pick's settings, not measured on Place yet.
place:
  normalize: false
  n_envs: 1
  net: [256, 256]
  batch_size: 256
  learning_rate: 3.0e-4
  buffer_size: 1000000
  learning_starts: 100
  train_freq: 1
  gradient_steps: 1
  tau: 0.005
  gamma: 0.99
  top_quantiles_to_drop: 2
  checkpoint_every: 5000
