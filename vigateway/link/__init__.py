"""The command link between the stack and the gateway: UDP or Unix datagrams.

``protocol`` is its messages (JSON or msgpack), ``auth`` the optional signing (HMAC-SHA256 with
a sequence number and an age), ``server`` the gateway's side (bounded per sender, with error
replies), ``client`` an asyncio client for stacks, tools and tests.
"""
