"""The dashboard at /ui: server-rendered pages (Jinja2) over the API's stores and keys, kept live with htmx."""
