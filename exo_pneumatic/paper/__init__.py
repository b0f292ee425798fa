"""The paper reproduction: the ``paper`` executable and its figures."""
