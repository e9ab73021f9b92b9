# train.sweep's paper_abm setting: the paper's agent-based simulation, whole 200 s episodes
# from the paper's start, a decision every 0.2 s = tau_p / 50 (1,000 per episode)
preset: paper_abm
r_int: 10.0
T: 200.0
decision_every: 0.2
