"""The recorder's reading of the graph's parameters, a part of :class:`.recorder.RecorderNode`:
each node's ``list_parameters`` then ``get_parameters`` services, asked once discovered, the
values written as the run's metadata (at the start and at the end); a request unanswered for
``RESEND_AFTER`` is sent again."""

from __future__ import annotations

import time

from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from ..core import topics
from ..core.config import RecorderParams

GRAPH_NODES = topics.CONTROL_NODES
#: [s] a parameter request unanswered this long is sent again (list and get are idempotent):
#: Fast DDS drops a response whose client reader the server has not matched yet (rmw_fastrtps
#: #390, #467), and a recorder that never got its answer never got ready (a clean clone's
#: real-time plant then waited for it, silent, for 120 s). An estimate: answers come in ms.
RESEND_AFTER = 2.0


class ParameterFetch:
    """Fetches the graph nodes' parameters (the node's state is in :class:`.recorder.RecorderNode`)."""

    def _graph_nodes_present(self) -> list[str]:
        """The graph's nodes this recorder knows of: by their names, as the publishers of the
        awaited topics (a node's name can be discovered after its endpoints: a run recorded
        without the position loop's parameters was seen), or as expected (the composed rig)."""
        names = {n for n, ns in self.get_node_names_and_namespaces() if ns == '/'}
        for topic in self.groups[RecorderParams].wait_for_topics:
            for info in self.get_publishers_info_by_topic(topic):
                if info.node_namespace == '/':
                    names.add(info.node_name)
        names.update(self.expected_nodes)
        return [n for n in GRAPH_NODES if n in names]

    def _fetch_parameters(self, kind: str) -> None:
        """Read every graph node's parameters through its services; written as metadata. A node
        whose service is not discovered yet is asked once it is (:meth:`_ask_parameters`)."""
        for node in self._graph_nodes_present():
            self._fetching.add((kind, node))
            self._to_ask.add((kind, node))
            self._names.pop((kind, node), None)
        self._ask_parameters()
        self._metadata(f'ehcascade_ros/{kind}/recorder', self.param_values())

    def _ask_parameters(self) -> None:
        """The requests whose service is there now: names (list), then values (get); those
        unanswered for RESEND_AFTER again."""
        now = time.monotonic()
        for key, (sent, client, future) in list(self._sent.items()):
            if now - sent > RESEND_AFTER:
                del self._sent[key]
                client.remove_pending_request(future)
                self.parameter_requests_resent += 1
                if key in self._names:
                    self._to_get[key] = self._names[key]
                else:
                    self._to_ask.add(key)
        self._get_values()
        for kind, node in sorted(self._to_ask):
            lister = self._param_clients.get(node)
            if lister is None:
                lister = self._param_clients[node] = self.create_client(
                    ListParameters, f'/{node}/list_parameters')
            if not lister.service_is_ready():
                continue          # a request to a service not matched yet can be lost
            self._to_ask.discard((kind, node))
            fut = lister.call_async(ListParameters.Request())
            self._sent[(kind, node)] = (time.monotonic(), lister, fut)
            fut.add_done_callback(lambda f, node=node, kind=kind: self._got_names(node, kind, f))

    def _got_names(self, node, kind, fut) -> None:
        key = (kind, node)
        if key not in self._fetching or key in self._names:    # (a re-sent request's answer)
            return
        self._sent.pop(key, None)
        self._names[key] = self._to_get[key] = list(fut.result().result.names)
        self._ask_parameters()

    def _get_values(self) -> None:
        for (kind, node), names in sorted(self._to_get.items()):
            getter = self._value_clients.get(node)
            if getter is None:
                getter = self._value_clients[node] = self.create_client(
                    GetParameters, f'/{node}/get_parameters')
            if not getter.service_is_ready():
                continue
            del self._to_get[(kind, node)]
            f2 = getter.call_async(GetParameters.Request(names=names))
            self._sent[(kind, node)] = (time.monotonic(), getter, f2)
            f2.add_done_callback(lambda f, node=node, kind=kind, names=names:
                                 self._got_values(node, kind, names, f))

    def _got_values(self, node, kind, names, fut) -> None:
        if (kind, node) not in self._fetching:                  # (a re-sent request's answer)
            return
        self._sent.pop((kind, node), None)
        values = {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values)}
        self._metadata(f'ehcascade_ros/{kind}/{node}', values)
        self._fetching.discard((kind, node))
