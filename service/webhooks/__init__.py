"""Webhooks to the Standard Webhooks spec: signed POSTs of events, from a durable outbox.

:mod:`~service.webhooks.signing` makes secrets and signs messages, :mod:`~service.webhooks.addresses`
decides which URLs and addresses may be reached (the SSRF checks), and :mod:`~service.webhooks.delivery`
is the loop that sends due messages and retries them. The tables are :class:`service.store.webhooks.WebhookStore`'s.
"""
