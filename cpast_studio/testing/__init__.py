"""Testing aids for the engine and for methods built on it; nothing at run time imports them.

- `host_reads.HostReads`: where a training step reads tensor values back to the host (each such
  read waits for a GPU): a method's author holds its step to none, on any device. It uses
  torch's dispatch-mode API (`torch.utils._python_dispatch`), which is why it stays out of the
  runtime.
- `headless_browser`: the viewer served by a command and opened in headless Chromium
  (Playwright), for end-to-end viewer tests and the viewer-overhead benchmark.
"""
