"""The fake-env fixtures of tests/ppo (one compile each, shared by both folders)."""

from tests.ppo.conftest import fake_complete, fake_env_cls, fake_truncate  # noqa: F401
