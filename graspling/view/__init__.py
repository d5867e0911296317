"""``graspling view``: a read-only page in the browser that shows the robots learn, live.

    graspling up &                      # or any running stack, simulated or not
    graspling view --port 8765          # then open http://127.0.0.1:8765/

:mod:`.scene` turns bus messages into what the page draws (bus-free, tested alone), :mod:`.watch` keeps
the newest of each for every robot namespace on the bus, :mod:`.app` serves them and the page
(``static/``), :mod:`.command` is the verb. The page draws with three.js and Chart.js (Debian's
``libjs-three`` and ``libjs-chart.js``, served from the system's copies: nothing is fetched online).
"""
