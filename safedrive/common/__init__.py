"""What every layer shares: the one-line errors, the validation rules under config keys, and the metric names."""
