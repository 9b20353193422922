# Scenarios like the suite's but not in it (model selection; see scenarios.validation_set).
name: validation
params:
  clutter_seeds: 6
