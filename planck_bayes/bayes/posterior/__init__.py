"""The posterior density of the detections (density.py), the globals' marginal
over the offsets, the noise hyperparameters' marginal, and the evidence."""
