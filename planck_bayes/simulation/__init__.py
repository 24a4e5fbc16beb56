"""The simulator: forward model plus noise, a detection list out."""
