"""The listening study: human votes per clip, collected in a browser, turned into rho*.

A lab registers listeners (``dnia annotate invite``), serves the web app
(``dnia annotate serve``), and the votes land in a SQL database, by default
SQLite at ``ROOT/votes/votes.sqlite``.  From there ``load_dataset`` and
``dnia eval`` take each voted clip's label distribution from the votes, and
``dnia annotate stats`` reports how far the listeners agree.

Modules, lightest first:

* :mod:`dnia.annotate.evidence`: the votes a root holds (standard library only;
  what the loader and the evaluation read), and rho* from them;
* :mod:`dnia.annotate.stats`, :mod:`dnia.annotate.dawid_skene`: agreement
  figures (Krippendorff's alpha, Fleiss' kappa, entropy) and the Dawid-Skene
  posterior and listener reliability;
* :mod:`dnia.annotate.tokens`, :mod:`dnia.annotate.assign`: secret links and
  which clip a listener hears next, with its option order;
* :mod:`dnia.annotate.tables`, :mod:`dnia.annotate.store`: the SQL schema and
  the vote store (SQLAlchemy; SQLite in WAL mode or PostgreSQL);
* :mod:`dnia.annotate.app`, :mod:`dnia.annotate.audio_route`,
  :mod:`dnia.annotate.serve`: the web app (Starlette, Jinja2 templates in
  ``templates/``) and the server.

Nothing here is imported by ``import dnia``; the web app and the store need
the ``annotate`` extra (``pip install 'dnia[annotate]'``).
"""
