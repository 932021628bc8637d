"""Closed-loop simulation: scenarios, continuous and sampled-time runs, Monte-Carlo batches."""
