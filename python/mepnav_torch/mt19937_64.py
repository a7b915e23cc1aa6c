"""std::mt19937_64 (the C++ standard fixes its output), so that the split and the shuffling are the
same numbers mepnav-train draws. Pure Python: about 1 s per 10^6 numbers."""

_MASK = (1 << 64) - 1
_N, _M = 312, 156
_A = 0xB5026F5AA96619E9
_UPPER, _LOWER = 0xFFFFFFFF80000000, 0x7FFFFFFF


class MT19937_64:
    def __init__(self, seed=5489):
        mt = [0] * _N
        mt[0] = seed & _MASK
        for i in range(1, _N):
            mt[i] = (6364136223846793005 * (mt[i - 1] ^ (mt[i - 1] >> 62)) + i) & _MASK
        self._mt, self._i = mt, _N

    def getstate(self):
        return list(self._mt), self._i

    def setstate(self, state):
        mt, i = state
        if len(mt) != _N or not 0 <= i <= _N:
            raise ValueError("not an MT19937_64 state")
        self._mt, self._i = list(mt), int(i)

    def _twist(self):
        mt = self._mt
        for i in range(_N):
            x = (mt[i] & _UPPER) | (mt[(i + 1) % _N] & _LOWER)
            y = x >> 1
            if x & 1:
                y ^= _A
            mt[i] = mt[(i + _M) % _N] ^ y
        self._i = 0

    def __call__(self):
        if self._i >= _N:
            self._twist()
        x = self._mt[self._i]
        self._i += 1
        x ^= (x >> 29) & 0x5555555555555555
        x ^= (x << 17) & 0x71D67FFFEDA60000
        x ^= (x << 37) & 0xFFF7EEE000000000
        x ^= x >> 43
        return x & _MASK
