"""The one forward model: geometry (phase and ordinate of a transit),
photometry (the disc in the beam, noise), ring perturbations."""
