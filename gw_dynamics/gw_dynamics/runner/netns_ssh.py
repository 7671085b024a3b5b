"""An OpenSSH server inside one host's network namespace, for ``scripts/netns_run.sh --ssh
HOST``: that host's processes are then started the way a real remote host's are, by the
host plan's ssh launcher (``ssh -tt DEST 'exec env ... CMD'``), and stopped by the hang-up
when the coordinator's ssh ends.

Everything is made for the one run, in its temporary directory: a host key and a client
key (ed25519, no passphrase), ``authorized_keys``, a ``known_hosts`` with the host key (the
client checks it strictly), the server's and the client's configuration. The server listens
on the host's address only, root logs in by key only, no PAM, no password. It runs in a
mount namespace of its own, where a tmpfs over ``/run`` gives it its privilege-separation
directory and, where this machine has no ``sshd`` user, a copy of ``/etc/passwd`` with one
is mounted over the file: nothing of the machine's own configuration is changed.

The server's binary: ``sshd`` on PATH, ``/usr/sbin/sshd``, or the copy that
``scripts/bootstrap.sh`` unpacks from Debian's package into ``.cache/sshd`` where there is
none (with the libraries it brought).
"""
from __future__ import annotations

import os
import pwd
import shlex
import shutil
import subprocess
import time
from pathlib import Path


def find_sshd() -> tuple[str, dict[str, str]] | None:
    """(path of an sshd, the environment it needs) or None."""
    for p in (shutil.which('sshd'), '/usr/sbin/sshd'):
        if p and os.access(p, os.X_OK):
            return p, {}
    cache = Path(os.environ.get('GW_REPO', Path(__file__).resolve().parents[3])) / '.cache' / 'sshd'
    p = cache / 'usr' / 'sbin' / 'sshd'
    if os.access(p, os.X_OK):
        libs = [str(d) for d in (cache / 'lib' / 'x86_64-linux-gnu', cache / 'usr' / 'lib' / 'x86_64-linux-gnu',
                                 cache / 'lib' / 'aarch64-linux-gnu', cache / 'usr' / 'lib' / 'aarch64-linux-gnu')
                if d.is_dir()]
        return str(p), {'LD_LIBRARY_PATH': ':'.join(libs)} if libs else {}
    return None


def missing() -> str | None:
    """Why an ssh host cannot be made here (None: it can)."""
    if find_sshd() is None:
        return ('no OpenSSH server here (sshd): install openssh-server, or let '
                'scripts/bootstrap.sh unpack it into .cache/sshd (needs apt-get)')
    for tool in ('ssh', 'ssh-keygen', 'unshare', 'mount'):
        if shutil.which(tool) is None:
            return f'{tool} is not installed (the ssh host needs it)'
    return None


class SshHost:
    """The server of one host (namespace ``ns``, ``address``) and the client configuration
    that reaches it; files in ``work`` (the run's temporary directory)."""

    def __init__(self, work: Path, host: str, ns: str, address: str):
        self.dir = work / f'ssh_{host}'
        self.host, self.ns, self.address = host, ns, address
        self.proc: subprocess.Popen | None = None
        self.destination = f'root@{address}'

    @property
    def client_config(self) -> Path:
        return self.dir / 'ssh_config'

    def start(self, timeout_s: float = 30.0, hide: Path | None = None) -> None:
        """Starts the server and waits until the client logs in (RuntimeError otherwise).
        ``hide``: a directory (existing) that the server and its sessions see as an empty
        private tmpfs (the coordinator's run directory, for an agent that must not share it)."""
        found = find_sshd()
        if found is None:
            raise RuntimeError(missing())
        sshd, sshd_env = found
        d = self.dir
        d.mkdir(mode=0o700, parents=True)
        for key in ('host_key', 'client_key'):
            r = subprocess.run(['ssh-keygen', '-q', '-t', 'ed25519', '-N', '', '-C', f'gw-{key}',
                                '-f', str(d / key)], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f'ssh-keygen could not make the {key.replace("_", " ")}: '
                                   f'{r.stderr.strip()[-300:]}')
        (d / 'authorized_keys').write_text((d / 'client_key.pub').read_text())
        host_pub = (d / 'host_key.pub').read_text().split()
        (d / 'known_hosts').write_text(f'{self.address} {host_pub[0]} {host_pub[1]}\n')
        (d / 'sshd_config').write_text(
            f'ListenAddress {self.address}\nPort 22\nHostKey {d / "host_key"}\n'
            f'AuthorizedKeysFile {d / "authorized_keys"}\nPermitRootLogin prohibit-password\n'
            'PasswordAuthentication no\nKbdInteractiveAuthentication no\nUsePAM no\n'
            'StrictModes no\nPidFile none\nPermitUserEnvironment no\nX11Forwarding no\n'
            'AllowTcpForwarding no\nPrintMotd no\nLogLevel ERROR\n')
        self.client_config.write_text(
            f'Host {self.address}\n  User root\n  IdentityFile {d / "client_key"}\n'
            '  IdentitiesOnly yes\n  PasswordAuthentication no\n'
            f'  UserKnownHostsFile {d / "known_hosts"}\n  GlobalKnownHostsFile /dev/null\n'
            '  StrictHostKeyChecking yes\n  LogLevel ERROR\n')
        mounts = 'mount -t tmpfs -o mode=755 gw-run /run && mkdir -m 755 /run/sshd'
        try:
            pwd.getpwnam('sshd')
        except KeyError:                  # the privilege-separation user, for sshd only
            passwd = d / 'passwd'
            passwd.write_text(Path('/etc/passwd').read_text().rstrip('\n') +
                              '\nsshd:x:65533:65534:gw-pointing test sshd:/run/sshd:/usr/sbin/nologin\n')
            mounts += f' && mount --bind {shlex.quote(str(passwd))} /etc/passwd'
        if hide is not None:
            mounts += f' && mount -t tmpfs -o mode=700 gw-hidden {shlex.quote(str(hide))}'
        script = f'{mounts} && exec {shlex.quote(sshd)} -D -e -f {shlex.quote(str(d / "sshd_config"))}'
        log = open(d / 'sshd.log', 'wb')
        self.proc = subprocess.Popen(
            ['ip', 'netns', 'exec', self.ns, 'unshare', '--mount', '--propagation', 'private',
             'sh', '-c', script], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            env={**os.environ, **sshd_env}, start_new_session=True)
        log.close()
        deadline = time.monotonic() + timeout_s
        why = ''
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f'sshd in {self.ns} ended at once (exit {self.proc.returncode}): '
                                   f'{(d / "sshd.log").read_text(errors="replace").strip()[-500:]}')
            left = max(1.0, deadline - time.monotonic())
            try:
                r = subprocess.run(['ssh', '-F', str(self.client_config), '-o', 'BatchMode=yes',
                                    '-o', 'ConnectTimeout=2', self.destination, 'true'],
                                   capture_output=True, text=True, timeout=min(10.0, left))
            except subprocess.TimeoutExpired:
                why = 'the server took the connection but did not answer'
                continue
            if r.returncode == 0:
                return
            why = r.stderr.strip()
            time.sleep(0.2)
        raise RuntimeError(f'cannot log in to the sshd of {self.ns} ({self.address}) within '
                           f'{timeout_s:g} s: {why[-300:]}')

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None
