"""The contract between the coordinator and its workers: request and result kinds (`kinds`), their
wire encoding (`wire`), the Zenoh keys and session settings where they meet (`keys`), the tasks
(`tasks`) and the policies (`policies`) both sides must agree on."""

from workers.contract import kinds  # noqa: E402, F401  (registers every kind, for decoding)
