"""Force-space evaluation (eval) and the results_raw.csv schema (results)."""
