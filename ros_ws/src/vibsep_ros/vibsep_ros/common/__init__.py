"""What the nodes share: node start-up, /diagnostics statuses, batched intake, sources, CDR, rate limits."""
