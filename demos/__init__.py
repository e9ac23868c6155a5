"""The gimpx demos (scripts run by `gimpx demo NAME`) and the shipped scenes (`scenes/`)."""
