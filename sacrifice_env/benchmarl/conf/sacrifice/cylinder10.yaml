# train.sweep's cylinder10 setting: the ten walkers of paper section 6.2, whole 200 s
# episodes, a decision every 0.4 s = tau_p / 50 (500 per episode)
preset: cylinder10
T: 200.0
decision_every: 0.4
