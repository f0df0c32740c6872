"""The researcher dashboard under /admin: its routes (router.py, with experiment_pages.py and
set_pages.py), what its pages share (rendering.py), researcher authentication (auth.py) and the
allow-list of public routes (public_routes.py). The work behind the pages is in the services."""
