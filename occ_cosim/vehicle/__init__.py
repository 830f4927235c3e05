"""The ego car and its controllers: the plant (single-track model, Fiala tyres), the lateral MPC and its
prediction model, the speed profile and P control, the wait for a gap in oncoming traffic."""
