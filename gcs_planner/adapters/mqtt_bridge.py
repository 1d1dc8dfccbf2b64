"""MQTT output adapter of the ground station (aiomqtt 2.5.1): JSON out, commands in.

``gcs-planner --mqtt mqtt://[user[:password]@]HOST[:PORT]`` publishes the fleet's state on
the topic tree of :mod:`protocol.mqtt_topics` (that module documents every topic, payload
and command) and accepts commands on ``cotrack/<fleet>/cmd``, each answered on
``cotrack/<fleet>/cmd/reply``.

The bridge never blocks or fails the planner:

- ``publish_*`` are plain (sync) methods called from the asyncio loop's thread. They
  encode the JSON and put it in a bounded pending map, then return. State-like topics
  (vehicle state, estimate, plan, metrics) are *coalesced*: a newer message for a topic
  still waiting replaces the older one (counted as ``superseded``), so while the broker is
  down the latest state per topic is kept. Events are queued individually; when the map is
  full the oldest pending message is dropped (counted as ``dropped``).
- One background task (``mqtt.bridge``) connects, publishes the retained ``online`` status
  (the broker's last will for this client is a retained ``offline``), subscribes to the
  command topic and drains the pending map. A lost or unreachable broker is logged and
  retried with exponential backoff (``reconnect_min_s`` .. ``reconnect_max_s``), then the
  status is republished and the command topic re-subscribed.
- Commands are validated here (:func:`protocol.mqtt_topics.parse_command`) and the valid
  ones are handed to the app's synchronous ``handler(cmd) -> dict | None``; its result is
  the reply's ``result``. A handler that raises, or returns ``{"ok": False, "error": ...}``,
  gives an error reply. Malformed messages get an error reply and are counted. Retained
  messages on the command topic are ignored (they would re-run on every reconnect).
- :meth:`MqttBridge.stop` publishes a retained ``offline`` (``"clean": true``) and
  disconnects cleanly; a crash leaves the will's ``"clean": false`` instead.

Counters for the run summary are in :attr:`MqttBridge.stats`.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import ssl
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import aiomqtt

from gcs_planner.contract import Decision, UavObs
from protocol.mqtt_topics import (
    CommandError,
    MqttUrl,
    Topics,
    decision_payload,
    encode,
    estimate_payload,
    event_payload,
    metrics_payload,
    parse_command,
    parse_mqtt_url,
    reply_payload,
    state_payload,
    status_payload,
)
from uavworld.arrays import F64

__all__ = ["BridgeConfig", "BridgeStats", "CommandHandler", "MqttBridge", "parse_mqtt_url"]

log = logging.getLogger(__name__)

#: ``handler(command) -> result``; ``command`` is validated and normalised (see protocol.mqtt_topics).
CommandHandler = Callable[[dict[str, Any]], Mapping[str, Any] | None]


@dataclass(frozen=True)
class BridgeConfig:
    """Connection and queueing settings.

    Attributes:
        url: the broker (see :func:`parse_mqtt_url`).
        fleet: topic namespace ``cotrack/<fleet>/...``.
        client_id: MQTT client identifier (default ``cotrack-gcs-<fleet>-<pid>``).
        qos: QoS of data messages (status and replies always use 1).
        keepalive_s: MQTT keepalive; the broker sends the will after ~1.5x this silence.
        max_pending: bound of the pending map (messages waiting to be sent).
        reconnect_min_s, reconnect_max_s: backoff between connection attempts.
        timeout_s: connect / qos-1 acknowledgement timeout.
    """

    url: MqttUrl
    fleet: str = "default"
    client_id: str | None = None
    qos: int = 0
    keepalive_s: int = 10
    max_pending: int = 1000
    reconnect_min_s: float = 0.2
    reconnect_max_s: float = 5.0
    timeout_s: float = 5.0

    def __post_init__(self) -> None:
        Topics(self.fleet)  # validates the fleet name
        if self.qos not in (0, 1, 2):
            raise ValueError(f"qos must be 0, 1 or 2, got {self.qos}")
        if self.max_pending < 1:
            raise ValueError("max_pending must be >= 1")
        if not 0 < self.reconnect_min_s <= self.reconnect_max_s:
            raise ValueError("need 0 < reconnect_min_s <= reconnect_max_s")
        if self.keepalive_s < 1 or self.timeout_s <= 0:
            raise ValueError("keepalive_s must be >= 1 and timeout_s > 0")

    @classmethod
    def from_url(cls, url: str, **kwargs: Any) -> BridgeConfig:
        """Config from an ``--mqtt`` URL (raises :class:`protocol.mqtt_topics.MqttUrlError`)."""
        return cls(parse_mqtt_url(url), **kwargs)


@dataclass
class BridgeStats:
    """Counters for the app's summary (``asdict``-able via :meth:`as_dict`)."""

    connected: bool = False
    connects: int = 0
    reconnects: int = 0
    connect_failures: int = 0
    disconnects: int = 0
    published: int = 0
    superseded: int = 0
    dropped: int = 0
    unencodable: int = 0
    commands_ok: int = 0
    commands_rejected: int = 0
    commands_malformed: int = 0

    def as_dict(self) -> dict[str, Any]:
        """The counters as a plain dict (for the run summary)."""
        return asdict(self)


@dataclass(frozen=True)
class _Msg:
    topic: str
    payload: bytes
    qos: int
    retain: bool


class MqttBridge:
    """Publishes the ground station's state to MQTT and serves the command topic.

    Use as ``async with MqttBridge(cfg, handler) as bridge:`` (or :meth:`start` /
    :meth:`stop`), from inside a running event loop.

    Args:
        config: broker and queueing settings.
        handler: the app's command handler (None: every command gets an error reply).
    """

    def __init__(self, config: BridgeConfig, handler: CommandHandler | None = None) -> None:
        self.config = config
        self.topics = Topics(config.fleet)
        self.stats = BridgeStats()
        self._handler = handler
        self._pending: OrderedDict[Any, _Msg] = OrderedDict()
        self._seq = itertools.count()
        self._wake: asyncio.Event | None = None
        self._stop_evt: asyncio.Event | None = None
        self._task: asyncio.Task[None] | None = None
        self._stopping = False
        self._ever_connected = False

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> MqttBridge:
        self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def start(self) -> asyncio.Task[None]:
        """Start the background task (idempotent). Must be called inside the event loop."""
        if self._task is None:
            self._wake = asyncio.Event()
            self._stop_evt = asyncio.Event()
            if self._pending:
                self._wake.set()
            self._task = asyncio.create_task(self._run(), name="mqtt.bridge")
        return self._task

    async def stop(self, timeout_s: float = 3.0) -> None:
        """Publish the retained clean ``offline``, flush what is pending, disconnect.

        Bounded by ``timeout_s``; after that the task is cancelled (nothing raises).
        """
        if self._task is None:
            return
        self._stopping = True
        assert self._wake is not None and self._stop_evt is not None
        self._wake.set()
        self._stop_evt.set()
        task, self._task = self._task, None
        try:
            await asyncio.wait_for(asyncio.shield(task), timeout_s)
        except TimeoutError:
            log.warning("mqtt: stop timed out after %.1f s; %d message(s) not sent", timeout_s, len(self._pending))
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        except Exception:  # the task failed: already logged
            log.exception("mqtt: bridge task ended with an error")
        self.stats.connected = False

    @property
    def pending(self) -> int:
        """Messages waiting to be sent."""
        return len(self._pending)

    # ------------------------------------------------------------------ publishing (sync, never blocks)

    def publish_json(self, topic: str, payload: Mapping[str, Any], *, coalesce: bool = True,
                     retain: bool = False, qos: int | None = None) -> bool:
        """Queue a JSON payload on ``topic``; returns False if it could not be encoded."""
        try:
            data = encode(payload)
        except (TypeError, ValueError) as exc:
            self.stats.unencodable += 1
            log.warning("mqtt: cannot encode payload for %s: %s", topic, exc)
            return False
        msg = _Msg(topic, data, self.config.qos if qos is None else qos, retain)
        key: Any = topic if coalesce else (topic, next(self._seq))
        if key in self._pending:
            self._pending[key] = msg  # keeps its place in the line; only the newest is sent
            self.stats.superseded += 1
        else:
            while len(self._pending) >= self.config.max_pending:
                self._pending.popitem(last=False)
                self.stats.dropped += 1
            self._pending[key] = msg
        if self._wake is not None:
            self._wake.set()
        return True

    def publish_state(self, t_s: float, uav: UavObs, **extra: object) -> None:
        """``cotrack/<fleet>/vehicle/<sysid>/state`` from a ``UavObs`` (+ fields like ``mode``)."""
        try:
            payload = state_payload(t_s, uav, **extra)
        except (TypeError, ValueError, AttributeError) as exc:
            self.stats.unencodable += 1
            log.warning("mqtt: bad vehicle state %r: %s", uav, exc)
            return
        self.publish_json(self.topics.state(uav.sysid), payload)

    def publish_states(self, t_s: float, uavs: Iterable[UavObs]) -> None:
        """:meth:`publish_state` for each UAV."""
        for u in uavs:
            self.publish_state(t_s, u)

    def publish_estimate(self, t_s: float, state: Sequence[float] | F64, cov: F64) -> None:
        """``cotrack/<fleet>/target/estimate``: state [x, y, vx, vy, ...] and its covariance."""
        try:
            payload = estimate_payload(t_s, state, cov)
        except (TypeError, ValueError, IndexError) as exc:
            self.stats.unencodable += 1
            log.warning("mqtt: bad estimate: %s", exc)
            return
        self.publish_json(self.topics.estimate, payload)

    def publish_plan(self, decision: Decision, method: str | None = None) -> None:
        """``cotrack/<fleet>/plan`` from a ``Decision``."""
        try:
            payload = decision_payload(decision, method)
        except (TypeError, ValueError, AttributeError) as exc:
            self.stats.unencodable += 1
            log.warning("mqtt: bad decision: %s", exc)
            return
        self.publish_json(self.topics.plan, payload)

    def publish_decision(self, decision: Decision, method: str | None = None) -> None:
        """Plan and target estimate of one ``Decision`` (the usual per-decision call)."""
        self.publish_plan(decision, method)
        self.publish_estimate(decision.t_s, decision.target_est, decision.target_est_cov)

    def publish_metrics(self, t_s: float, **scalars: float) -> None:
        """``cotrack/<fleet>/metrics``: ``{"t": t_s, name: value, ...}``."""
        try:
            payload = metrics_payload(t_s, scalars)
        except (TypeError, ValueError) as exc:
            self.stats.unencodable += 1
            log.warning("mqtt: bad metrics: %s", exc)
            return
        self.publish_json(self.topics.metrics, payload)

    def publish_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """``cotrack/<fleet>/events`` (queued individually, never coalesced)."""
        self.publish_json(self.topics.events, event_payload(t_s, text, level), coalesce=False)

    # ------------------------------------------------------------------ commands

    def handle_command(self, raw: bytes | str) -> dict[str, Any]:
        """Validate and execute one command message; returns the reply payload (counted)."""
        try:
            cid, cmd = parse_command(raw)
        except CommandError as exc:
            self.stats.commands_rejected += 1
            self.stats.commands_malformed += 1
            log.warning("mqtt: rejected command: %s", exc)
            return reply_payload(getattr(exc, "cmd_id", None), False, str(exc))
        if self._handler is None:
            self.stats.commands_rejected += 1
            return reply_payload(cid, False, "this ground station accepts no commands")
        try:
            result = self._handler(dict(cmd))
        except Exception as exc:  # the app's handler must not kill the bridge
            self.stats.commands_rejected += 1
            log.warning("mqtt: command %s failed: %s", cmd, exc)
            return reply_payload(cid, False, f"{type(exc).__name__}: {exc}")
        res = dict(result) if result is not None else {}
        if res.get("ok", True) is False:
            self.stats.commands_rejected += 1
            err = res.pop("error", None) or "refused"
            res.pop("ok", None)
            return reply_payload(cid, False, str(err), res or None)
        res.pop("ok", None)
        res.pop("error", None)
        self.stats.commands_ok += 1
        log.info("mqtt: command %s ok", cmd)
        return reply_payload(cid, True, None, res or None)

    # ------------------------------------------------------------------ background task

    def _client(self) -> aiomqtt.Client:
        cfg, url = self.config, self.config.url
        will = aiomqtt.Will(self.topics.status, encode(status_payload(cfg.fleet, False, clean=False)),
                            qos=1, retain=True)
        return aiomqtt.Client(
            url.host, url.port, username=url.username, password=url.password,
            identifier=cfg.client_id or f"cotrack-gcs-{cfg.fleet}-{os.getpid()}",
            will=will, keepalive=cfg.keepalive_s, timeout=cfg.timeout_s,
            tls_context=ssl.create_default_context() if url.tls else None,
            max_queued_incoming_messages=256, logger=log.getChild("aiomqtt"),
        )

    async def _run(self) -> None:
        delay = self.config.reconnect_min_s
        while not self._stopping:
            connected = False
            try:
                async with self._client() as client:
                    connected = True
                    self._on_connected()
                    delay = self.config.reconnect_min_s
                    await client.publish(self.topics.status, encode(status_payload(self.config.fleet, True)),
                                         qos=1, retain=True)
                    await client.subscribe(self.topics.cmd, qos=1)
                    await self._serve(client)
            except aiomqtt.MqttError as exc:
                if connected:
                    self.stats.disconnects += 1
                    log.warning("mqtt: lost the broker at %s (%s); reconnecting", self.config.url, exc)
                else:
                    self.stats.connect_failures += 1
                    lvl = logging.WARNING if self.stats.connect_failures == 1 else logging.DEBUG
                    log.log(lvl, "mqtt: broker %s unreachable (%s); retrying (up to every %.1f s)",
                            self.config.url, exc, self.config.reconnect_max_s)
            finally:
                self.stats.connected = False
            if self._stopping:
                break
            assert self._stop_evt is not None
            with contextlib.suppress(TimeoutError, asyncio.TimeoutError):
                await asyncio.wait_for(self._stop_evt.wait(), delay)
            delay = min(self.config.reconnect_max_s, delay * 2.0)
        log.info("mqtt: bridge stopped (%s)", self.stats.as_dict())

    def _on_connected(self) -> None:
        self.stats.connected = True
        self.stats.connects += 1
        if self._ever_connected:
            self.stats.reconnects += 1
        self._ever_connected = True
        log.info("mqtt: connected to %s (fleet %r)", self.config.url, self.config.fleet)

    async def _serve(self, client: aiomqtt.Client) -> None:
        pub = asyncio.create_task(self._publisher(client), name="mqtt.bridge.publish")
        rx = asyncio.create_task(self._receiver(client), name="mqtt.bridge.commands")
        try:
            done, _ = await asyncio.wait({pub, rx}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in (pub, rx):
                if not t.done():
                    t.cancel()
            results = await asyncio.gather(pub, rx, return_exceptions=True)
        for r in results:
            if isinstance(r, BaseException) and not isinstance(r, asyncio.CancelledError):
                raise r

    async def _publisher(self, client: aiomqtt.Client) -> None:
        assert self._wake is not None
        while True:
            while self._pending:
                key, msg = next(iter(self._pending.items()))
                await client.publish(msg.topic, msg.payload, qos=msg.qos, retain=msg.retain)
                if self._pending.get(key) is msg:
                    del self._pending[key]
                self.stats.published += 1
            if self._stopping:
                await client.publish(self.topics.status, encode(status_payload(self.config.fleet, False)),
                                     qos=1, retain=True)
                return
            self._wake.clear()
            await self._wake.wait()

    async def _receiver(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            if not message.topic.matches(self.topics.cmd):
                continue
            if message.retain:
                self.stats.commands_rejected += 1
                log.warning("mqtt: ignored a retained command on %s", message.topic)
                continue
            raw = message.payload if isinstance(message.payload, (bytes, str)) else str(message.payload)
            reply = self.handle_command(raw)
            await client.publish(self.topics.cmd_reply, encode(reply), qos=1)
