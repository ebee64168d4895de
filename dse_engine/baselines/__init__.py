"""The estimators engineers know (centralised Kalman, the Kalman consensus filter), compared on equal draws."""
