"""External viewers: the Foxglove layout (:mod:`trapctl.viewers.layout`), the log's channels
as the live view serves them (:mod:`trapctl.viewers.channels`) and the live view over the
Foxglove WebSocket protocol (:mod:`trapctl.viewers.live`, needs the ``live`` extra).

Importing this package imports none of them.
"""
