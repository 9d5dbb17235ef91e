"""The lab's console: one browser page to set, watch and stop the field (``magtwin console``, ``docs/console.md``).

``controller`` is the instrument behind the page (a ``VectorMagnet`` with a live view, Go, Stop, Park), ``server``
its Starlette routes, ``security`` who may use them, ``scene_json`` the twin as the page draws it,
``direction_map`` the directions a setup reaches; ``static/`` the page (three.js vendored, MIT).
"""
