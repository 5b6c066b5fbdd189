"""The recorder's reading of the graph's parameters, a part of :class:`.recorder.RecorderNode`:
each node's ``list_parameters`` then ``get_parameters`` services, asked once discovered, the
values written as the run's metadata (at the start and at the end); a request unanswered is
sent again (:class:`.wiring.Requests`)."""

from __future__ import annotations

from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from ..core import topics
from ..core.config import RecorderParams

GRAPH_NODES = topics.CONTROL_NODES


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
        self._ask_parameters()
        self._metadata(f'ehcascade_ros/{kind}/recorder', self.param_values())

    def _ask_parameters(self) -> None:
        """The requests whose service is there now: names (list), then values (get)."""
        self._get_values()
        for kind, node in sorted(self._to_ask):
            lister = self._param_clients.get(node)
            if lister is None:
                lister = self._param_clients[node] = self.create_client(
                    ListParameters, f'/{node}/list_parameters')
            if not lister.service_is_ready():
                continue          # a request to a service not matched yet can be lost
            self._to_ask.discard((kind, node))
            self.requests.send((kind, node), lister, ListParameters.Request(),
                               lambda f, node=node, kind=kind: self._got_names(node, kind, f))

    def _got_names(self, node, kind, fut) -> None:
        self._to_get[(kind, node)] = list(fut.result().result.names)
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
            self.requests.send((kind, node), getter, GetParameters.Request(names=names),
                               lambda f, node=node, kind=kind, names=names:
                               self._got_values(node, kind, names, f))

    def _got_values(self, node, kind, names, fut) -> None:
        values = {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values)}
        self._metadata(f'ehcascade_ros/{kind}/{node}', values)
        self._fetching.discard((kind, node))
