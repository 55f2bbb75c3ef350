"""Field dashboard: a live top-down view of a team for whoever runs the session.

``state`` folds the team's messages (VIO, ranges, estimates, rounds, ground truth) into snapshots;
``web`` serves the page and pushes snapshots with server-sent events; ``feed`` subscribes to the
team's MQTT topics. Run it with ``locar dashboard``.
"""
