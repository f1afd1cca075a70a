"""Identity and access for the live system (extra ``live``: the ``cryptography`` package).

* :mod:`.pki`: a development CA, one certificate per node, the bank's Ed25519 signing key, a
  policy and passwords, in one folder (``teleseg pki init DIR``); loading such a folder
  (also one whose CA and certificates a production user brought);
* :mod:`.zenoh_config`: the Zenoh configuration a node generates from it: TLS links with
  mutual authentication (or user/password over TLS), access control that denies by default;
* :mod:`.envelope`: every message between Remote and Edge signed with the sender's
  certificate key and numbered per session and sender (a replay is refused);
* :mod:`.banksig`: the bank signed by the Cloud, verified against a pinned public key.

See ``docs/security.md``.
"""
