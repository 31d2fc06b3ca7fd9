"""The operator's web console (``rig serve``): the job store and the station, in a browser.

- :mod:`rig.web.app`: the Starlette application and what it owns (:class:`rig.web.console.Console`);
- :mod:`rig.web.console`: the station side: job workers, interlocks, the frame;
- :mod:`rig.web.worker`: the process that runs one job (``python -m rig.web.worker``);
- :mod:`rig.web.api`: the JSON API under ``/api/`` (docs/WEB.md);
- :mod:`rig.web.events`: the server-sent event stream;
- :mod:`rig.web.pages`: the HTML pages (``templates/``, ``static/``);
- :mod:`rig.web.auth`: the token and the origin checks;
- :mod:`rig.web.live`: what a page shows beyond the job status: progress, laser position, pictures, toolpaths.
"""
