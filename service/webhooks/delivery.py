"""The delivery loop: an asyncio task of the service process that POSTs due outbox messages.

Each round claims due messages (:meth:`service.store.webhooks.WebhookStore.claim_due`, in a thread so that the
event loop never waits on the database) and sends them concurrently with one ``httpx.AsyncClient``.
Before each attempt the URL's host is resolved and checked again (:mod:`service.webhooks.addresses`),
and the request goes to the checked address itself, with the URL's host in ``Host`` and, for
https, as the TLS server name, so that a second resolution can never lead elsewhere.

A 2xx delivers the message. A timeout, a connection error or any other answer is retried after
an exponential backoff with jitter, or after the answer's ``Retry-After`` (seconds or an HTTP
date); a 410 Gone fails the message and disables its endpoint; after ``DSE_WEBHOOK_MAX_ATTEMPTS``
attempts the message fails.
"""

from __future__ import annotations

import asyncio
import logging
import random
import time
from contextlib import suppress
from datetime import UTC, datetime, timedelta
from email.utils import parsedate_to_datetime

import httpx

from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.store.records import MessageStatus
from service.store.webhooks import Attempt, Claimed, WebhookStore
from service.webhooks import signing
from service.webhooks.addresses import AddressPolicy, IPAddress, Refused, Target

logger = logging.getLogger(__name__)

BATCH = 20  # messages sent at once by one round
USER_AGENT = "dse-webhooks"


def backoff(number: int, base: float, cap: float, rng: random.Random) -> float:
    """Seconds before the retry that follows attempt ``number``: base·2^(number−1), capped, times a jitter in [½, 1]."""
    return min(cap, base * 2 ** (number - 1)) * rng.uniform(0.5, 1.0)


def retry_after(value: str | None, now: datetime) -> float | None:
    """The seconds a ``Retry-After`` header asks for (delta-seconds or an HTTP date); None without a valid one."""
    if not value:
        return None
    value = value.strip()
    if value.isdigit():
        return float(value)
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - now).total_seconds())


def outcome(
    number: int, status_code: int | None, wait: float | None, settings: Settings, now: datetime, rng: random.Random
) -> tuple[MessageStatus, datetime | None, bool]:
    """What follows attempt ``number`` (its status code, None after a transport error): the message's
    state, when it is tried again, and whether the endpoint is disabled."""
    if status_code is not None and 200 <= status_code < 300:
        return MessageStatus.DELIVERED, None, False
    if status_code == 410:
        return MessageStatus.FAILED, None, True
    if number >= settings.webhook_max_attempts:
        return MessageStatus.FAILED, None, False
    if wait is None:
        wait = backoff(number, settings.webhook_backoff_seconds, settings.webhook_max_backoff_seconds, rng)
    return MessageStatus.PENDING, now + timedelta(seconds=min(wait, settings.webhook_max_backoff_seconds)), False


def _pinned(url: httpx.URL, address: IPAddress) -> httpx.URL:
    return url.copy_with(host=str(address))


async def send(client: httpx.AsyncClient, policy: AddressPolicy, message: Claimed, timeout: float) -> httpx.Response:
    """POST the message to the checked address of its URL's host; raises Refused or an httpx error."""
    target: Target = policy.target(message.url)  # the allowed hosts may have changed since it was registered
    addresses = await policy.resolve(target)
    url = httpx.URL(message.url)
    headers = signing.headers(message.secret, message.id, int(time.time()), message.body)
    headers["user-agent"] = USER_AGENT
    headers["host"] = url.netloc.decode("ascii")
    extensions = {"sni_hostname": target.host} if target.scheme == "https" else {}
    return await client.post(
        _pinned(url, addresses[0]), content=message.body, headers=headers, extensions=extensions, timeout=timeout
    )


class DeliveryLoop:
    """Started and stopped by the app's lifespan; several service processes may each run one."""

    def __init__(self, database: Database, settings: Settings, rng: random.Random | None = None):
        self.store = WebhookStore(database)
        self.settings = settings
        self.policy = AddressPolicy.of(settings)
        self.rng = rng or random.Random()
        self._stopping = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name="webhook-delivery")

    async def stop(self) -> None:
        """Let the round in flight end (an attempt takes at most the timeout), then stop."""
        self._stopping.set()
        if self._task is None:
            return
        try:
            await asyncio.wait_for(self._task, self.settings.webhook_timeout_seconds + 5)
        except TimeoutError:
            logger.warning("the webhook delivery loop did not stop in time; its claimed messages are retried later")

    async def _run(self) -> None:
        # trust_env=False: an environment proxy would connect on our behalf, past the address checks.
        async with httpx.AsyncClient(trust_env=False, follow_redirects=False) as client:
            while not self._stopping.is_set():
                try:
                    sent = await self.round(client)
                except Exception:
                    logger.exception("webhook delivery round failed; trying again")
                    sent = 0
                if not sent:
                    with suppress(TimeoutError):
                        await asyncio.wait_for(self._stopping.wait(), self.settings.webhook_poll_seconds)

    async def round(self, client: httpx.AsyncClient) -> int:
        """Claim the due messages and attempt each once; how many were attempted."""
        lease = timedelta(seconds=self.settings.webhook_timeout_seconds + 30)
        claimed = await asyncio.to_thread(self.store.claim_due, utc_now(), BATCH, lease)
        await asyncio.gather(*(self.attempt(client, message) for message in claimed))
        return len(claimed)

    async def attempt(self, client: httpx.AsyncClient, message: Claimed) -> None:
        started, clock = utc_now(), time.monotonic()
        status_code, error, wait = None, None, None
        try:
            response = await send(client, self.policy, message, self.settings.webhook_timeout_seconds)
            status_code = response.status_code
            wait = retry_after(response.headers.get("retry-after"), utc_now())
        except Refused as refused:
            error = f"refused: {refused}"
        except httpx.TimeoutException:
            error = f"timed out after {self.settings.webhook_timeout_seconds:g} s"
        except httpx.HTTPError as failure:
            error = f"{type(failure).__name__}: {failure}".rstrip(": ")
        now = utc_now()
        ends, next_retry_at, disable = outcome(message.number, status_code, wait, self.settings, now, self.rng)
        attempt = Attempt(started, time.monotonic() - clock, status_code, error, ends, next_retry_at, disable)
        if not await asyncio.to_thread(self.store.record_attempt, message, attempt, now):
            logger.warning(
                "webhook message %s was claimed again before attempt %d was recorded", message.id, message.number
            )
