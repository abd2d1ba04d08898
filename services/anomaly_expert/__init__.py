"""The local anomaly expert (MAH tier 2): cheap diagnosis of skill failures."""
