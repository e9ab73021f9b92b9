# train.sweep's paper_abm setting: the paper's agent-based simulation, 40 s training
# episodes (2,000 steps of 0.02 s), a decision every step
preset: paper_abm
r_int: 10.0
T: 40.0
decision_every: 0.0
