"""Research tooling outside the stimulus code (the code hash does not cover it): runner tuning,
validation runs, the injection comparison, and the reports and figures written to docs/."""
