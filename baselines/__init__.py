"""Methods the paper compares against: SUMT, GD, PIDNN, the centralized KF."""
