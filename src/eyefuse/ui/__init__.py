"""The operator's page: watch every camera live, mark the target, start, pause, STOP.

A local web app (Starlette + uvicorn, plain HTML/JS, nothing fetched from the internet)
that joins a networked rig (`eyefuse.nodes`) as one more node: `eyefuse ui` beside a
running rig, `eyefuse demo --ui` with the simulated rig. `docs/ui.md` says how to use it.
The `ui` extra installs what it needs: `pip install 'eyefuse[ui,nodes]'`.
"""
