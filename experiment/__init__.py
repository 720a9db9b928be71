"""What runs the experiment: configuration, demonstrations, training, rollouts, the studies.

Reading order: after the method (`moh.py`, `flow.py`, `consensus.py`, `policy.py`) and the toy
(`toy_env.py`, `experts.py`); `train_toy.py` drives it. It imports the method and the toy, never
`evidence/` (the script hands it the figure functions it draws with), and its code is what a
result's fingerprint covers (`experiment/provenance.py`).
"""
