"""The participant side: the pages (router.py), the participant API (api.py, schemas.py), and the
rules behind them: who may take part and which condition they get (assignment.py), what their
trial shows and what they did in it (trials.py), and the refusals (errors.py)."""
