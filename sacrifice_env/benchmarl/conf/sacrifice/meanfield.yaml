# train.sweep's meanfield setting: Fig. 4's parameters, whole 1000 s episodes from the
# paper's start, a decision every 2 s (500 per episode)
preset: meanfield
r_int: 1.0
T: 1000.0
decision_every: 2.0
