# train.sweep's cylinder10 setting: the ten walkers of paper section 6.2, 100 s episodes
# (1,000 steps of 0.1 s), a decision every step
preset: cylinder10
T: 100.0
decision_every: 0.0
