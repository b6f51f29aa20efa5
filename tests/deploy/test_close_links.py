"""`deploy.link.close_links`: every link closed at once. cflib's ``close_link`` can take a second
(it joins its incoming-packet thread), and thirty links closed in turn outlasted the launcher's
wait for `deploy fly`."""

import logging
import threading
import time
from types import SimpleNamespace

from deploy.link import close_links


class SlowLink:
    def __init__(self, name: str, close_s: float, fails: bool = False) -> None:
        self.cfg = SimpleNamespace(id=name)
        self.close_s, self.fails, self.closed = close_s, fails, threading.Event()

    def close(self) -> None:
        time.sleep(self.close_s)
        if self.fails:
            raise RuntimeError("the dongle is gone")
        self.closed.set()


def test_thirty_slow_links_close_together_and_one_that_fails_is_logged(caplog):
    links = [SlowLink(f"cf{i}", 0.5) for i in range(29)] + [SlowLink("cf29", 0.1, fails=True)]
    t0 = time.monotonic()
    with caplog.at_level(logging.ERROR, logger="deploy"):
        close_links(links)
    took = time.monotonic() - t0
    assert all(link.closed.is_set() for link in links[:29])
    assert took < 5.0, took  # in turn: 14.6 s
    assert "cf29: closing the link failed: the dongle is gone" in caplog.text


def test_a_link_that_will_not_close_is_named_and_not_waited_for(caplog):
    stuck, quick = SlowLink("cf1", 30.0), SlowLink("cf2", 0.0)
    t0 = time.monotonic()
    with caplog.at_level(logging.ERROR, logger="deploy"):
        close_links([stuck, quick], timeout_s=0.5)
    assert time.monotonic() - t0 < 5.0
    assert quick.closed.is_set()
    assert "cf1: its link did not close within 0.5 s" in caplog.text
