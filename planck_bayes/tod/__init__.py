"""Time-ordered data: time streams with an attitude, and the detection step
that turns them into the detection list the estimators read."""
