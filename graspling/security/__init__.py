"""A bus that lets no one in uninvited: identities, their credentials and the access-control policy.

- :mod:`.policy` derives who may publish, serve, subscribe and query each key from the key table
  (``shared/keys.py``); it imports nothing of zenoh and is tested without a bus.
- :mod:`.secrets` writes the credentials (once), the router's config with the policy, and one complete
  zenoh client config per identity into a secrets folder (``graspling up --secure``).
- :mod:`.exposure` tells a loopback endpoint from one other machines reach, and a secure router config
  from an open one (``graspling up`` and ``graspling router`` refuse to expose an open router).

docs/security.md says why and how.
"""
