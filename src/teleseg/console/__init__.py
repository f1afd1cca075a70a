"""The operator's console in the browser (``teleseg console``, extra ``console``).

:mod:`.server` runs the Remote node with a small web server (``websockets`` alone serves the
page and its WebSocket); :mod:`.operator` turns the page's pointer samples into the Remote's
strokes at the bank's rate; ``static/`` holds the page (plain HTML, CSS and JavaScript: no
CDN, no build step, works offline).
"""
