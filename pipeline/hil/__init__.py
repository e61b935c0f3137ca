"""The HiL software models (engine, vehicle) and the bench simulated with them in the loop."""
