"""Planning: MPPI over action sequences, scored through the learned model."""
